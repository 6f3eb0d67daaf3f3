import pytest
import torch

from flymimic.nn import checkpoint
from flymimic.nn.cnn_head import CNNHead, CNNHeadConfig, ConvSequenceModel, conv_output_size


def n_params(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def test_parameter_count_matches_table_4_3():
    head = CNNHead()  # 144x256x3
    assert n_params(head.convs) == 103_652  # Table 4.2: "103.7k"
    assert head.flat_size == 1248  # Table 4.3
    assert n_params(head) == 263_524  # with the 1248 -> 128 dense layer


def test_feature_map_shapes_follow_table_4_3():
    head = CNNHead().eval()
    maps = head.feature_maps(torch.zeros(2, 144, 256, 3))
    # the "Input Dim." column of Table 4.3, then the last output
    assert [tuple(m.shape[1:]) for m in maps] == [
        (24, 70, 126),
        (36, 33, 61),
        (48, 15, 29),
        (64, 13, 27),
        (16, 6, 13),
    ]
    assert head(torch.zeros(2, 144, 256, 3)).shape == (2, 128)


@pytest.mark.parametrize("size", [(72, 128), (96, 160), (61, 61)])
def test_flatten_size_follows_resolution(size):
    head = CNNHead(CNNHeadConfig(height=size[0], width=size[1])).eval()
    h, w = conv_output_size(*size)
    assert head.flat_size == 16 * h * w
    assert head(torch.randint(0, 256, (3, *size, 3))).shape == (3, 128)


def test_too_small_frame_is_refused_by_name():
    with pytest.raises(ValueError, match="too small"):
        CNNHead(CNNHeadConfig(height=60, width=64))


def test_wrong_frame_shape_names_expected():
    with pytest.raises(ValueError, match=r"\[N, 144, 256, 3\]"):
        CNNHead()(torch.zeros(1, 3, 144, 256))


def test_input_scaled_then_normalised_per_channel():
    head = CNNHead(CNNHeadConfig(height=64, width=64))
    head.set_normalisation([0.5, 0.25, 0.0], [0.25, 1.0, 4.0])
    frames = torch.full((1, 64, 64, 3), 255.0)
    x = head.normalise(frames)
    assert x.shape == (1, 3, 64, 64)
    assert torch.allclose(
        x[0, :, 0, 0], torch.tensor([(1 - 0.5) / 0.5, (1 - 0.25) / 1.0, 1.0 / 2.0])
    )


def test_normalisation_is_saved_with_the_checkpoint(tmp_path):
    torch.manual_seed(0)
    model = ConvSequenceModel.build("gru", 4, head={"height": 64, "width": 96}, units=8)
    model.head.set_normalisation([0.1, 0.2, 0.3], [0.01, 0.02, 0.03])
    checkpoint.save(model, tmp_path / "ck")
    config = checkpoint.read_config(tmp_path / "ck")
    assert config["kind"] == "conv_sequence_model"
    assert config["head"]["height"] == 64 and config["input_size"] == 128
    back = checkpoint.load(tmp_path / "ck")
    assert isinstance(back, ConvSequenceModel)
    assert torch.allclose(back.head.var, torch.tensor([0.01, 0.02, 0.03]))
    for a, b in zip(model.state_dict().values(), back.state_dict().values(), strict=True):
        assert torch.equal(a, b)


def test_plain_sequence_checkpoints_still_load(tmp_path):
    from flymimic.nn import build

    m = build("lstm", 5, 2, units=4)
    checkpoint.save(m, tmp_path / "seq")
    assert checkpoint.read_config(tmp_path / "seq")["kind"] == "sequence_model"
    assert type(checkpoint.load(tmp_path / "seq")) is type(m)


def test_frozen_head_gets_no_gradient_and_keeps_eval_mode():
    torch.manual_seed(0)
    model = ConvSequenceModel.build("gru", 4, head={"height": 64, "width": 96}, units=8)
    frames = torch.rand(2, 3, 64, 96, 3) * 255
    model.eval()
    before, _ = model(frames)
    model.freeze_head()
    model.train()  # the trainer calls this every epoch: the core trains, the head stays in eval
    assert model.core.training and not model.head.training
    y, _ = model(frames)
    y.square().sum().backward()
    assert all(p.grad is None for p in model.head.parameters())
    assert all(p.grad is not None for p in model.core.parameters())
    model.eval()
    after, _ = model(frames)
    torch.testing.assert_close(after, before)  # freezing changes nothing the model computes


def test_fresh_head_keeps_the_signal_through_five_relu_layers():
    # He init: the mean square of each ReLU layer's output stays of the order of its input's
    # (PyTorch's default init loses ~3x per layer; then the features barely depend on the frame)
    torch.manual_seed(0)
    head = CNNHead(CNNHeadConfig(height=72, width=128)).eval()
    head.set_normalisation(
        [0.5] * 3, [1.0 / 12] * 3
    )  # uniform pixels: unit variance after normalising
    frames = torch.randint(0, 256, (16, 72, 128, 3)).float()
    with torch.no_grad():
        x = head.normalise(frames)
        for m in head.feature_maps(frames):
            ratio = float(m.pow(2).mean() / x.pow(2).mean())
            assert 0.2 < ratio < 5.0, ratio
        features = head(frames)
    assert float(features.std(0).mean()) > 0.1  # the features tell the frames apart
