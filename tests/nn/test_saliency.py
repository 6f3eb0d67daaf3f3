import torch

from flymimic.nn.cnn_head import CNNHead, CNNHeadConfig
from flymimic.nn.saliency import head_saliency, upsample_ones, visual_backprop

# a [[1, 2], [3, 4]] map through a 3x3, stride-2 all-ones transposed convolution, by hand:
# output pixel (i, j) sums the map cells whose 3x3 window (rows 2p..2p+2, cols 2q..2q+2) covers it
BY_HAND = torch.tensor(
    [
        [1, 1, 3, 2, 2],
        [1, 1, 3, 2, 2],
        [4, 4, 10, 6, 6],
        [3, 3, 7, 4, 4],
        [3, 3, 7, 4, 4],
    ],
    dtype=torch.float32,
)


def test_one_layer_network_against_hand_computed_map():
    conv = torch.nn.Conv2d(1, 2, 3, stride=2, bias=False)
    with torch.no_grad():
        conv.weight[0].fill_(1.0)  # channel 0: window sums
        conv.weight[1].fill_(-1.0)  # channel 1: negative sums, zero after the ReLU
    x = torch.zeros(1, 1, 5, 5)
    # corners each lie in exactly one window:
    # window sums [[2, 4], [6, 8]] -> channel mean [[1, 2], [3, 4]]
    x[0, 0, 0, 0], x[0, 0, 0, 4], x[0, 0, 4, 0], x[0, 0, 4, 4] = 2, 4, 6, 8
    maps = [torch.relu(conv(x))]
    assert torch.equal(maps[0].mean(1)[0], torch.tensor([[1.0, 2.0], [3.0, 4.0]]))
    raw = visual_backprop(maps, [(3, 2)], (5, 5), normalise=False)
    assert torch.equal(raw[0], BY_HAND)
    s = visual_backprop(maps, [(3, 2)], (5, 5))
    assert torch.allclose(s[0], (BY_HAND - 1) / 9)


def test_two_layers_multiply_into_the_map_above():
    h1 = torch.rand(1, 3, 5, 5)
    h2 = torch.rand(1, 4, 2, 2)
    s = visual_backprop([h1, h2], [(1, 1), (3, 2)], (5, 5), normalise=False)
    want = upsample_ones(h1.mean(1) * upsample_ones(h2.mean(1), 3, 2, (5, 5)), 1, 1, (5, 5))
    assert torch.allclose(s, want)


def test_output_padding_reaches_odd_sizes():
    # a valid 5x5/2 conv maps 144 -> 70 and 143 -> 70; both must come back to their own size
    assert upsample_ones(torch.ones(1, 70, 126), 5, 2, (144, 256)).shape == (1, 144, 256)
    assert upsample_ones(torch.ones(1, 70, 126), 5, 2, (143, 255)).shape == (1, 143, 255)


def test_cnn_head_saliency_shape_and_range():
    torch.manual_seed(0)
    head = CNNHead(CNNHeadConfig(height=72, width=128)).eval()
    s = head_saliency(head, torch.randint(0, 256, (2, 72, 128, 3)).float())
    assert s.shape == (2, 72, 128)
    assert float(s.min()) == 0.0 and abs(float(s.max()) - 1.0) < 1e-6
