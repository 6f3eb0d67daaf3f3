"""Invariants every sequence model keeps: the DESIGN.md contract, per-sample timespans,
checkpoints."""

import json

import pytest
import torch

import flymimic
from flymimic.nn import available, build, model_class

SMALL = {
    "lstm": {"units": 6},
    "gru": {"units": 6},
    "ctrnn": {"units": 6},
    "gruode": {"units": 6},
    "tcn": {"filters": 5, "dilations": [1, 2, 4]},
    "ltc": {"units": 6},
    "ncp": {
        "inter_neurons": 5,
        "command_neurons": 4,
        "sensory_fanout": 2,
        "inter_fanout": 2,
        "motor_fanin": 2,
    },
    "cfc": {"units": 6, "backbone_units": 5},
    "sparse_cfc": {
        "inter_neurons": 5,
        "command_neurons": 4,
        "sensory_fanout": 2,
        "inter_fanout": 2,
        "motor_fanin": 2,
    },
}
IN, OUT = 4, 3


def test_registry_lists_every_model_of_the_thesis():
    assert set(available()) == set(SMALL)


def _model(name, **extra):
    torch.manual_seed(0)
    return build(name, IN, OUT, **{**SMALL[name], **extra}).eval()


def _state_close(a, b, atol=1e-6):
    a = a if isinstance(a, tuple) else (a,)
    b = b if isinstance(b, tuple) else (b,)
    return all(torch.allclose(x, y, atol=atol) for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize("name", sorted(SMALL))
def test_step_equals_forward(name):
    model = _model(name)
    x = torch.randn(2, 7, IN)
    ts = torch.rand(2, 7) + 0.3
    with torch.no_grad():
        y, final = model(x, timespans=ts)
        state = model.initial_state(2)
        ys = []
        for t in range(7):
            y_t, state = model.step(x[:, t], state, ts[:, t])
            ys.append(y_t)
    assert y.shape == (2, 7, OUT)
    assert torch.allclose(torch.stack(ys, 1), y, atol=1e-6)
    assert _state_close(state, final)


@pytest.mark.parametrize("name", sorted(SMALL))
def test_forward_in_chunks_continues_from_the_state(name):
    model = _model(name)
    x = torch.randn(2, 9, IN)
    with torch.no_grad():
        y, _ = model(x)
        y1, s = model(x[:, :4])
        y2, _ = model(x[:, 4:], s)
    assert torch.allclose(torch.cat([y1, y2], 1), y, atol=1e-6)


@pytest.mark.parametrize("name", [n for n in sorted(SMALL) if model_class(n).continuous_time])
def test_timespans_apply_per_sample(name):
    """A batch with different timespans per sample equals each sample run alone."""
    model = _model(name)
    x = torch.randn(3, 5, IN)
    ts = torch.tensor([[0.2] * 5, [1.0] * 5, [2.5, 0.1, 1.0, 3.0, 0.5]])
    with torch.no_grad():
        y, _ = model(x, timespans=ts)
        alone = torch.cat([model(x[i : i + 1], timespans=ts[i : i + 1])[0] for i in range(3)])
        y_unit, _ = model(x)
        y_one, _ = model(x, timespans=torch.ones(3, 5))
    assert torch.allclose(y, alone, atol=1e-6)
    assert torch.allclose(y_unit, y_one, atol=1e-6)  # the default timespan is 1


@pytest.mark.parametrize("name", [n for n in sorted(SMALL) if model_class(n).continuous_time])
def test_elapsed_time_changes_the_continuous_time_models(name):
    model = _model(name)
    x = torch.randn(1, 5, IN)
    with torch.no_grad():
        fast, _ = model(x, timespans=0.1)
        slow, _ = model(x, timespans=3.0)
    assert not torch.allclose(fast, slow, atol=1e-4)


@pytest.mark.parametrize("name", sorted(SMALL))
def test_every_parameter_gets_a_gradient(name):
    model = _model(name).train()
    y, _ = model(torch.randn(2, 6, IN), timespans=torch.rand(2, 6) + 0.5)
    y.pow(2).sum().backward()
    for pname, p in model.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), pname
        assert p.grad.abs().sum() > 0, pname


@pytest.mark.parametrize("name", sorted(SMALL))
def test_save_load_round_trips_bit_for_bit(name, tmp_path):
    model = _model(name)
    flymimic.save(model, tmp_path / "ckpt")
    loaded = flymimic.load(tmp_path / "ckpt").eval()
    assert type(loaded) is type(model)
    for (k, a), (k2, b) in zip(
        model.state_dict().items(), loaded.state_dict().items(), strict=True
    ):
        assert k == k2 and torch.equal(a, b), k
    x = torch.randn(2, 5, IN)
    with torch.no_grad():
        assert torch.equal(model(x)[0], loaded(x)[0])
    config = json.loads((tmp_path / "ckpt" / "config.json").read_text())
    assert config["name"] == name and config["format_version"] == 1


def test_wired_models_keep_their_wiring_through_a_checkpoint(tmp_path):
    model = build("ncp", 10, 2, seed=123)
    flymimic.save(model, tmp_path / "m")
    loaded = flymimic.load(tmp_path / "m")
    assert loaded.wiring == model.wiring


def test_dropout_is_applied_in_training_and_not_in_eval():
    model = build(
        "cfc", IN, OUT, units=6, backbone_units=32, backbone_layers=1, backbone_dropout=0.5
    )
    x = torch.randn(2, 5, IN)
    model.train()
    assert not torch.equal(model(x)[0], model(x)[0])
    model.eval()
    assert torch.equal(model(x)[0], model(x)[0])


def test_tcn_step_buffer_has_the_receptive_field():
    model = _model("tcn")
    state = model.initial_state(1)
    assert [s.shape[-1] for s in state] == [1, 1, 2, 2, 4, 4]


def test_bad_input_is_refused_with_a_clear_message():
    model = _model("cfc")
    with pytest.raises(ValueError, match=r"expected input of shape \[B, T, 4\], got \(2, 3\)"):
        model(torch.zeros(2, 3))
    with pytest.raises(ValueError, match=r"timespans of shape \[B, T\] = \[2, 3\]"):
        model(torch.zeros(2, 3, IN), timespans=torch.ones(3, 2))
    with pytest.raises(ValueError, match="unknown sequence model 'transformer'; available: "):
        build("transformer", 3, 2)
    with pytest.raises(TypeError, match="cfc hyperparameter hidden: unknown key; allowed: units"):
        build("cfc", 3, 2, hidden=5)
    with pytest.raises(TypeError, match="cfc hyperparameter units: expected an integer, got 'x'"):
        build("cfc", 3, 2, units="x")
    with pytest.raises(ValueError, match="unknown mode 'fast'"):
        build("cfc", 3, 2, mode="fast")


def test_load_refuses_what_is_not_a_checkpoint(tmp_path):
    with pytest.raises(FileNotFoundError, match="config.json is missing"):
        flymimic.load(tmp_path)
    (tmp_path / "config.json").write_text('{"format_version": 99}')
    with pytest.raises(ValueError, match="format_version 99 is not supported"):
        flymimic.load(tmp_path)


@pytest.mark.parametrize("name", ["ltc", "ncp", "sparse_cfc"])
def test_inference_cache_follows_parameter_updates(name):
    """Derived parameter tensors are cached without autograd; an optimiser step must refresh
    them."""
    model = _model(name)
    x = torch.randn(2, 4, IN)
    with torch.no_grad():
        before = model(x)[0]
    optimiser = torch.optim.SGD(model.parameters(), lr=0.5)
    model(x)[0].sum().backward()
    optimiser.step()
    with torch.no_grad():
        after = model(x)[0]
    reference = model(x)[0].detach()  # grad enabled: computed from scratch, no cache
    assert not torch.allclose(before, after)
    assert torch.allclose(after, reference, atol=1e-6)


def test_inference_cache_follows_a_dtype_change():
    model = _model("ncp")
    x = torch.randn(1, 3, IN)
    with torch.no_grad():
        model(x)
        model.double()
        y = model(x.double())[0]
    assert y.dtype == torch.float64


def test_step_refuses_a_wrong_input_size():
    for name in ("cfc", "tcn", "ltc"):
        with pytest.raises(ValueError, match=r"step: expected x_t of shape \[B, 4\]"):
            _model(name).step(torch.zeros(1, 5))


@pytest.mark.parametrize("mixed_memory", [False, True])
def test_sparse_cfc_output_map_reaches_beyond_the_motor_neurons_range(mixed_memory):
    # a wired CfC's motor neurons lie in (-1, 1): with z-scored targets it could never command
    # more than one standard deviation from the mean (the drone could not stop or turn hard)
    bare = _model("sparse_cfc", output_mapping="none", mixed_memory=mixed_memory)
    mapped = _model("sparse_cfc", mixed_memory=mixed_memory)
    assert mapped.load_state_dict(bare.state_dict(), strict=False).missing_keys == [
        "readout.weight",
        "readout.bias",
    ]
    x = 50 * torch.randn(3, 6, IN)
    with torch.no_grad():
        y_bare, _ = bare(x)
        assert torch.equal(mapped(x)[0], y_bare)  # identity at initialisation
        mapped.readout.weight.fill_(2.0)
        mapped.readout.bias.fill_(1.0)
        y_mapped, _ = mapped(x)
        y_step, _ = mapped.step(x[:, 0], None, None)
    assert y_bare.abs().max() <= 1.0
    assert torch.allclose(y_mapped, 2 * y_bare + 1, atol=1e-6) and y_mapped.max() > 1.0
    assert torch.allclose(y_step, y_mapped[:, 0], atol=1e-6)
    with pytest.raises(ValueError, match="output_mapping must be one of"):
        _model("sparse_cfc", output_mapping="tanh")


@pytest.mark.parametrize("name", ["ltc", "ncp", "sparse_cfc"])
def test_output_scale_multiplies_the_motor_states_at_initialisation(name):
    # the motor neurons' states lie in about (-1, 1): a scale s lets a fresh model's outputs
    # reach +- s (z-scored drone labels reach 3-5 std), everything else initialised as before
    default, scaled = _model(name), _model(name, output_scale=3.0)
    weight = "readout.weight" if name == "sparse_cfc" else "output_w"
    default_params, scaled_params = default.state_dict(), scaled.state_dict()
    assert torch.equal(default_params[weight], torch.ones(OUT))  # ncps's initial value
    assert torch.equal(scaled_params[weight], torch.full((OUT,), 3.0))
    for key, value in default_params.items():
        if key != weight:
            assert torch.equal(scaled_params[key], value), key
    x = 50 * torch.randn(2, 6, IN)
    with torch.no_grad():
        y, state = default(x)
        y_scaled, state_scaled = scaled(x)
        y_step, _ = scaled.step(x[:, 0], None, None)
    assert _state_close(state, state_scaled)  # the motor states themselves are unchanged
    assert torch.allclose(y_scaled, 3.0 * y, atol=1e-6)
    assert y.abs().max() <= 1.0  # the motor states' own range
    assert torch.allclose(y_step, y_scaled[:, 0], atol=1e-6)


@pytest.mark.parametrize("name", ["ncp", "sparse_cfc"])
def test_output_scale_is_refused_without_an_output_map_or_when_not_positive(name):
    with pytest.raises(ValueError, match="needs output_mapping"):
        _model(name, output_mapping="none", output_scale=2.0)
    with pytest.raises(ValueError, match="output_scale must be > 0"):
        _model(name, output_scale=0.0)
    assert _model(name, output_mapping="none").name == name  # the default scale needs no map


def test_output_scale_survives_a_checkpoint(tmp_path):
    model = _model("ncp", output_scale=3.0)
    flymimic.save(model, tmp_path / "m")
    loaded = flymimic.load(tmp_path / "m")
    assert loaded.config.output_scale == 3.0
    assert torch.equal(loaded.output_w, model.output_w)


@pytest.mark.parametrize("name", ["ltc", "ncp"])
def test_time_unit_divides_the_timespans(name):
    # timespans in seconds at 10 Hz with time_unit 0.1 integrate as ncps's unit steps do
    default, framed = _model(name), _model(name, time_unit=0.1)
    x = torch.randn(2, 6, IN)
    seconds = 0.1 * (torch.rand(2, 6) + 0.5)
    with torch.no_grad():
        y_framed, _ = framed(x, timespans=seconds)
        y_units, _ = default(x, timespans=seconds / 0.1)
        y_seconds, _ = default(x, timespans=seconds)
        y_step, _ = framed.step(x[:, 0], None, seconds[:, 0])
    assert torch.allclose(y_framed, y_units, atol=1e-6)
    assert not torch.allclose(y_framed, y_seconds, atol=1e-3)
    assert torch.allclose(y_step, y_framed[:, 0], atol=1e-6)
    with pytest.raises(ValueError, match="time_unit must be > 0"):
        _model(name, time_unit=0.0)
