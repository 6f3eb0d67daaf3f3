"""An exported fly policy samples the eager actor's actions when given the same draws, and
reads the action the world executed (clipped by a wall) as the eager actor does."""

import numpy as np
import pytest
import torch

from flymimic.deploy.runtime import OnnxPolicy
from flymimic.export.exporter import write_graph
from flymimic.export.fly_graph import draw_noise, fly_policy_graph
from flymimic.flies.policies.learned import SRNNActor, VRNNActor
from flymimic.nn import build_policy
from flymimic.train.data import Normaliser

FLIES, STEPS = 2, 200
WALL = 1.0  # raw units: the stand-in world clips every action to [-WALL, WALL]


def _normaliser():
    return Normaliser(
        list(np.linspace(-1, 1, 151)), list(np.linspace(0.5, 2, 151)), [0.1] * 9, [2.0] * 9
    )


@pytest.fixture(scope="module")
def srnn(tmp_path_factory):
    torch.manual_seed(1)
    model = build_policy("srnn", 151, 9, units=8, bins=7)
    actor = SRNNActor(model, _normaliser())
    graph = fly_policy_graph(actor, batch=FLIES)
    return actor, graph, write_graph(graph, "onnx", tmp_path_factory.mktemp("fly") / "srnn.onnx")


@pytest.fixture(scope="module")
def vrnn(tmp_path_factory):
    torch.manual_seed(0)
    model = build_policy(
        "vrnn", 151, 9, hidden_size=8, head_units=8, gaussian_size=4, discrete_size=3,
        decoder="mixture", mixture_components=3,
    )  # fmt: skip
    actor = VRNNActor(model, _normaliser())
    graph = fly_policy_graph(actor, batch=FLIES)
    return actor, graph, write_graph(graph, "onnx", tmp_path_factory.mktemp("fly") / "vrnn.onnx")


def test_vrnn_actions_equal_the_actor_with_the_same_draws_over_200_steps(vrnn):
    actor, graph, path = vrnn
    policy = OnnxPolicy(path, kind="fly_policy")
    eager_draws, onnx_draws = torch.Generator().manual_seed(5), torch.Generator().manual_seed(5)
    noise_names = [p.name for p in graph.inputs if p.role == "noise"]
    state, worst = actor.model.initial_state(FLIES), 0.0
    for _ in range(STEPS):
        x = torch.randn(FLIES, 151)
        y, state = actor.act(x, state, eager_draws)
        draws = [n.numpy() for n in draw_noise(graph, onnx_draws)]
        noise = dict(zip(noise_names, draws, strict=True))
        action = policy.step({"x": x.numpy(), **noise})["action"]
        worst = max(worst, float(np.abs(action - y.numpy()).max()))
    assert worst <= 1e-5


def _closed_loop(actor, graph, path, feed_back=True, steps=STEPS):
    """Eager actor and exported file side by side, each world clipping its own actions to the
    wall and (if ``feed_back``) handing the executed action back; the worst action difference
    and the share of actions the wall clipped."""
    policy = OnnxPolicy(path, kind="fly_policy")
    eager_draws, onnx_draws = torch.Generator().manual_seed(5), torch.Generator().manual_seed(5)
    noise_names = [p.name for p in graph.inputs if p.role == "noise"]
    inputs = torch.Generator().manual_seed(6)
    state, worst, clipped = actor.model.initial_state(FLIES), 0.0, 0.0
    for _ in range(steps):
        x = torch.randn(FLIES, 151, generator=inputs)
        y, state = actor.act(x, state, eager_draws)
        state = actor.executed(state, y.clamp(-WALL, WALL))
        draws = [n.numpy() for n in draw_noise(graph, onnx_draws)]
        noise = dict(zip(noise_names, draws, strict=True))
        action = policy.step({"x": x.numpy(), **noise})["action"]
        if feed_back:
            policy.executed(np.clip(action, -WALL, WALL))
        worst = max(worst, float(np.abs(action - y.numpy()).max()))
        clipped += float((y.abs() > WALL).double().mean()) / steps
    return worst, clipped


@pytest.mark.parametrize(
    "name",
    [
        # an export and 250 steps of the stochastic RNN (~15 s): CI runs it after the default
        # suite
        pytest.param("srnn", marks=pytest.mark.slow),
        "vrnn",
    ],
)
def test_in_a_closed_loop_that_clips_the_exported_policy_reads_the_executed_action(name, request):
    actor, graph, path = request.getfixturevalue(name)
    worst, clipped = _closed_loop(actor, graph, path)
    assert clipped > 0.2  # the wall changes many actions, so the feedback matters
    assert worst <= 1e-5
    ignored, _ = _closed_loop(actor, graph, path, feed_back=False, steps=50)
    assert ignored > 1e-2  # fed its own unclipped action instead, the file acts otherwise


def test_the_executed_port_says_what_it_feeds_back_and_where_it_starts(vrnn):
    _, _, path = vrnn
    policy = OnnxPolicy(path)
    (port,) = policy.ports("feedback")
    assert port["name"] == "executed" and port["feeds_back"] == "action"
    assert port["initial"] == [0.1] * 9  # raw units of the models' normalised zero
    assert set(policy.state) == {"state_recurrent_h", "state_z"}  # y is the input now
    np.testing.assert_array_equal(policy.feedback["executed"], np.full((FLIES, 9), 0.1, np.float32))


def test_noise_ports_name_their_distributions_and_numpy_draws_fit_them(vrnn):
    _, _, path = vrnn
    policy = OnnxPolicy(path)
    assert [(p["name"], p["distribution"]) for p in policy.ports("noise")] == [
        ("noise_latent_normal", "normal"),
        ("noise_latent_gumbel", "gumbel"),
        ("noise_component_gumbel", "gumbel"),
        ("noise_action_normal", "normal"),
    ]
    draws = policy.draw_noise(np.random.default_rng(0))
    out = policy.step({"x": np.zeros((FLIES, 151), np.float32), **draws})
    assert out["action"].shape == (FLIES, 9) and np.isfinite(out["action"]).all()
    assert set(policy.state) == {"state_recurrent_h", "state_z"}
