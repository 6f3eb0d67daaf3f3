"""The exported drone policy flies like the LearnedPolicy it came from, and refuses bad input."""

import pickle

import numpy as np
import pytest
import torch

from flymimic.deploy.runtime import OnnxPolicy, PolicyFileError, PolicyInputError
from flymimic.drone.policies.learned import load_policy
from flymimic.drone.policies.onnx import (
    OnnxPolicyFactory,
    RealtimeDronePolicy,
    load_onnx_policy,
)
from flymimic.export.drone_graph import drone_policy_graph
from flymimic.export.exporter import load_exported, write_graph
from flymimic.export.graphs import flatten_state
from tests.export.conftest import PREMOVE

STEPS = 200


def _frames(seed, steps=STEPS):
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 256, (144, 256, 3), dtype=np.uint8)
    for k in range(steps):  # a drifting scene, so the recurrent state matters
        yield np.roll(base, k, axis=1), 0.1 + 0.02 * (k % 3)


def test_onnx_commands_equal_the_learned_policy_over_200_frames(drone_onnx):
    direct, exported = load_policy(PREMOVE), load_onnx_policy(drone_onnx)
    direct.reset()
    exported.reset()
    worst = max(
        float(np.abs(exported.act(f, dt) - direct.act(f, dt)).max()) for f, dt in _frames(0)
    )
    assert worst <= 1e-5


@pytest.mark.slow
@pytest.mark.parametrize(
    "core,hparams",
    [("ltc", {"units": 8}), ("ncp", {"output_scale": 3.0, "time_unit": 0.1})],
    ids=["ltc", "ncp"],
)
def test_a_fresh_small_policy_at_the_head_resolution_agrees_too(tmp_path, core, hparams):
    from flymimic.drone.policies.learned import LearnedPolicy, pixel_policy_model

    torch.manual_seed(0)
    model = pixel_policy_model(core, height=72, width=128, **hparams)
    direct = LearnedPolicy(model, [0.5, 0.0, 0.0, 0.0], [2.0, 0.1, 0.1, 0.3])
    graph = drone_policy_graph(direct, frame_size=(72, 128))
    exported = load_onnx_policy(write_graph(graph, "onnx", tmp_path / f"{core}.onnx"))
    direct.reset()
    exported.reset()
    for f, dt in _frames(1, steps=20):
        f = f[::2, ::2]
        np.testing.assert_allclose(exported.act(f, dt), direct.act(f, dt), atol=1e-5)


@torch.no_grad()
def test_torch_format_commands_equal_the_learned_policy(tmp_path):
    direct = load_policy(PREMOVE)
    graph = drone_policy_graph(direct)
    module, meta = load_exported(write_graph(graph, "torch", tmp_path / "premove.pt2"))
    assert meta["flymimic.kind"] == "drone_policy"
    assert meta["flymimic.frame_size"] == "[144, 256]"
    direct.reset()
    state = flatten_state(direct.model.initial_state(1))
    for f, dt in _frames(2, steps=20):
        command, *state = module(torch.from_numpy(f)[None], torch.tensor([dt]), *state)
        np.testing.assert_allclose(command[0].numpy(), direct.act(f, dt), atol=1e-5)


def test_the_folded_first_convolution_equals_conv1_of_the_normalised_frame():
    from flymimic.export.drone_graph import folded_first_conv
    from flymimic.nn.cnn_head import CNNHead, CNNHeadConfig

    torch.manual_seed(0)
    head = CNNHead(CNNHeadConfig(height=72, width=128)).eval()
    head.set_normalisation([0.2, 0.5, 0.7], [0.01, 0.09, 0.2])  # not the defaults
    pixels = torch.randint(0, 256, (2, 72, 128, 3), dtype=torch.uint8)
    with torch.no_grad():
        eager = head.convs[0](head.normalise(pixels))
        folded = folded_first_conv(head)(pixels.permute(0, 3, 1, 2).float())
    torch.testing.assert_close(folded, eager, rtol=1e-5, atol=1e-4)


def test_the_exported_graph_normalises_no_pixel_before_the_first_convolution(drone_onnx):
    import onnx

    ops = [n.op_type for n in onnx.load(str(drone_onnx)).graph.node]
    before = ops[: ops.index("Conv")]
    assert "Sub" not in before and "Div" not in before and "Resize" in before


def test_metadata_names_kind_units_frame_size_and_state(drone_onnx):
    meta = OnnxPolicy(drone_onnx).metadata
    assert meta["kind"] == "drone_policy" and meta["model"] == "cfc"
    assert meta["frame_size"] == [144, 256] and meta["head_size"] == [72, 128]
    assert "m/s" in meta["units"]["command"] and meta["units"]["timespan"] == "s"
    assert meta["state"] == [{"input": "state_h", "output": "state_h_next", "shape": [1, 8]}]


@pytest.mark.parametrize(
    "frame, found",
    [
        (np.zeros((72, 128, 3), np.uint8), "uint8 [1, 72, 128, 3]"),
        (np.zeros((144, 256, 3), np.float32), "float32 [1, 144, 256, 3]"),
    ],
)
def test_a_frame_of_the_wrong_shape_or_dtype_is_refused_in_one_line(drone_onnx, frame, found):
    policy = load_onnx_policy(drone_onnx)
    with pytest.raises(PolicyInputError) as err:
        policy.act(frame, 0.1)
    message = str(err.value)
    assert "\n" not in message
    assert "expected uint8 [1, 144, 256, 3]" in message and f"found {found}" in message


def test_a_file_of_another_kind_or_major_version_is_refused(drone_onnx):
    with pytest.raises(PolicyFileError, match="kind 'drone_policy'; expected 'fly_policy'"):
        OnnxPolicy(drone_onnx, kind="fly_policy")
    with pytest.raises(PolicyFileError, match="major version 7 expected"):
        OnnxPolicy(drone_onnx, version="7.0.0")


def test_policy_factory_recognises_an_onnx_file_and_pickles(drone_onnx):
    from flymimic.drone.eval.cells import policy_factory

    factory = policy_factory(drone_onnx, serve_rate=50.0)
    assert isinstance(factory, OnnxPolicyFactory) and factory.rate_hz == 50.0
    again = pickle.loads(pickle.dumps(factory))
    policy = again(0)
    assert isinstance(policy, RealtimeDronePolicy) and policy.rate_hz == 50.0
    policy.reset()
    assert policy.act(np.zeros((144, 256, 3), np.uint8), 0.1).shape == (4,)
    assert policy.realtime_record()["steps"] == 1


def test_a_bad_frame_through_the_runner_is_the_same_one_line_error(drone_onnx):
    policy = RealtimeDronePolicy(drone_onnx, rate_hz=200.0)
    policy.reset()
    with pytest.raises(PolicyInputError) as err:
        policy.act(np.zeros((144, 256, 3), np.float32), 0.1)
    assert "\n" not in str(err.value) and "found float32 [1, 144, 256, 3]" in str(err.value)


def test_the_runner_gives_onnxruntimes_commands_and_times_every_step(drone_onnx):
    direct, timed = load_onnx_policy(drone_onnx), RealtimeDronePolicy(drone_onnx, rate_hz=500.0)
    direct.reset()
    timed.reset()
    for f, dt in _frames(3, steps=20):
        np.testing.assert_array_equal(timed.act(f, dt), direct.act(f, dt))
    record = timed.realtime_record()
    assert record["steps"] == record["frames_received"] == len(record["latencies_ms"]) == 20
    assert record["frames_dropped"] == 0 and timed.realtime_record() is None


def test_drone_fly_flies_an_onnx_file_through_the_runner_at_serve_rate(drone_onnx):
    from flymimic.drone.cli import FlyOptions, _fly_factory

    factory, name = _fly_factory(FlyOptions(policy=[str(drone_onnx)], serve_rate=25.0))
    assert isinstance(factory(0), RealtimeDronePolicy) and factory.rate_hz == 25.0
    assert name == "premove.onnx"


@pytest.mark.slow  # two flights in the world (~15 s): CI runs it after the default suite
def test_a_flight_through_the_runner_flies_onnxruntimes_commands_and_records_latency(
    drone_onnx, tmp_path
):
    from flymimic.drone.eval.protocol import balanced_flights, run_flights, summarise
    from flymimic.drone.world.drone_world import WorldConfig

    flights, config = balanced_flights(1, 0, 10.0), WorldConfig(renderer="tiny")
    direct = OnnxPolicyFactory(drone_onnx)  # onnxruntime called by the simulator
    served = OnnxPolicyFactory(drone_onnx, rate_hz=200.0)  # through the real-time runner
    (plain,) = run_flights("training_woods", direct, flights, world_cfg=config)
    (timed,) = run_flights("training_woods", served, flights, world_cfg=config)
    assert plain.realtime is None
    assert timed.commands == plain.commands and timed.outcome == plain.outcome
    record = timed.realtime
    assert record["rate_hz"] == 200.0
    assert record["steps"] == record["frames_received"] == len(timed.commands) > 0
    assert record["frames_dropped"] == 0 and len(record["latencies_ms"]) == record["steps"]
    assert record["latency_median_ms"] <= record["latency_p99_ms"] <= record["latency_max_ms"]
    pooled = summarise([timed], "training_woods", "premove")["realtime"]
    assert pooled["steps"] == record["steps"] and "deadline_misses" in pooled
    assert "realtime" not in summarise([plain], "training_woods", "premove")


@pytest.mark.slow
def test_flights_through_onnx_end_as_the_direct_flights(drone_onnx):
    from flymimic.drone.eval.cells import policy_factory
    from flymimic.drone.eval.protocol import balanced_flights, run_flights
    from flymimic.drone.world.drone_world import WorldConfig

    flights = balanced_flights(2, 0, 10.0)
    config = WorldConfig(renderer="tiny")
    direct = run_flights("training_woods", policy_factory(PREMOVE), flights, world_cfg=config)
    onnx = run_flights(
        "training_woods", policy_factory(drone_onnx, serve_rate=200.0), flights, world_cfg=config
    )
    assert [r.outcome for r in onnx] == [r.outcome for r in direct]
    for a, b in zip(onnx, direct, strict=True):
        np.testing.assert_allclose(np.asarray(a.path), np.asarray(b.path), atol=1e-3)
