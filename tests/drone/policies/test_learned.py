import json

import numpy as np
import pytest
import torch

from flymimic.drone.policies.learned import (
    LearnedPolicy,
    PolicyFactory,
    load_policy,
    pixel_policy_model,
)
from flymimic.nn import checkpoint

H, W = 64, 96  # small frames keep the test fast; the head's shapes at 144x256 are in tests/nn


def frames(b: int, t: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (b, t, H, W, 3), dtype=np.uint8)


@pytest.mark.parametrize(
    "core,hparams",
    [
        ("cfc", {"units": 8}),
        ("lstm", {"units": 8}),
        ("ncp", {}),
        ("tcn", {"filters": 8, "dilations": [1, 2]}),
    ],
)
def test_act_over_frames_equals_forward(core, hparams):
    torch.manual_seed(0)
    model = pixel_policy_model(core, H, W, **hparams).eval()
    policy = LearnedPolicy(model)
    x = frames(3, 6)
    dts = np.random.default_rng(1).uniform(0.05, 0.15, (3, 6))
    policy.reset()
    acted = np.stack([policy.act(x[:, t], dts[:, t]) for t in range(6)], axis=1)
    with torch.no_grad():
        ts = torch.tensor(dts, dtype=torch.float32) if model.continuous_time else None
        y, _ = model(torch.from_numpy(x).float(), None, ts)
    assert acted.shape == (3, 6, 4)
    np.testing.assert_allclose(acted, y.numpy(), rtol=1e-4, atol=1e-5)


def test_single_flight_act_and_reset():
    torch.manual_seed(0)
    policy = LearnedPolicy(pixel_policy_model("gru", H, W, units=8))
    x = frames(1, 4)[0]
    policy.reset()
    first = [policy.act(f, 0.1) for f in x]
    assert first[0].shape == (4,) and first[0].dtype == np.float64
    policy.reset()
    again = [policy.act(f, 0.1) for f in x]
    np.testing.assert_allclose(first, again, rtol=1e-6)  # reset clears the state
    assert not np.allclose(first[0], first[-1])  # and the state is carried within a flight
    with pytest.raises(ValueError, match="reset"):
        policy.act(frames(2, 1)[:, 0], 0.1)  # a batch of 2 after a flight of 1


def test_outputs_are_denormalised_and_frames_resized():
    torch.manual_seed(0)
    model = pixel_policy_model("gru", H, W, units=8)
    plain, scaled = LearnedPolicy(model), LearnedPolicy(model, [1, 2, 3, 4], [2, 2, 2, 2])
    big = np.random.default_rng(0).integers(0, 256, (2 * H, 2 * W, 3), dtype=np.uint8)
    a, b = plain.act(big, 0.1), scaled.act(big, 0.1)  # 128x192 frames into a 64x96 head
    np.testing.assert_allclose(b, a * 2 + [1, 2, 3, 4], rtol=1e-5)


@pytest.mark.parametrize(
    "core,hparams",
    [("ncp", {}), ("ncp", {"output_scale": 3.0}), ("sparse_cfc", {"output_scale": 3.0})],
)
def test_save_load_round_trip_from_checkpoint_and_run_folder(tmp_path, core, hparams):
    torch.manual_seed(0)
    model = pixel_policy_model(core, H, W, **hparams).eval()
    best = tmp_path / "run" / "checkpoints" / "best"
    checkpoint.save(model, best)
    (best / "normalisation.json").write_text(
        json.dumps(
            {
                "input_mean": None,
                "input_std": None,
                "target_mean": [0.5, 0, 0, 0],
                "target_std": [2, 1, 1, 1],
            }
        )
    )
    x = frames(1, 5, seed=3)[0]
    want = LearnedPolicy(model, [0.5, 0, 0, 0], [2, 1, 1, 1])
    for source in (best, tmp_path / "run"):
        got = load_policy(source)
        want.reset()
        got.reset()
        for f in x:
            np.testing.assert_allclose(got.act(f, 0.1), want.act(f, 0.1), rtol=1e-6, atol=1e-7)
        assert got.model.core.config.output_scale == hparams.get("output_scale", 1.0)
    policy = PolicyFactory(tmp_path / "run")(seed=0)
    assert isinstance(policy, LearnedPolicy)


def test_load_refuses_a_plain_sequence_model(tmp_path):
    from flymimic.nn import build

    checkpoint.save(build("gru", 128, 4, units=4), tmp_path / "seq")
    with pytest.raises(ValueError, match="not a drone policy"):
        load_policy(tmp_path / "seq")


def test_fly_cli_flies_a_saved_policy(tmp_path):
    from flymimic.common.cli import UsageError
    from flymimic.drone import cli
    from flymimic.drone.eval.protocol import FlightSpec, run_flights
    from flymimic.drone.world.drone_world import WorldConfig

    torch.manual_seed(0)
    checkpoint.save(pixel_policy_model("cfc", H, W, units=8), tmp_path / "ck")
    factory = cli._policy_factory(str(tmp_path / "ck"))
    assert isinstance(factory, PolicyFactory)
    from flymimic.drone.eval.protocol import ProtocolConfig

    cfg = ProtocolConfig(reach_timeout_s=1.0, hold_s=0.5)
    res = run_flights(
        "training_woods", factory, [FlightSpec(seed=0)], cfg, WorldConfig(renderer="tiny")
    )
    assert (
        res[0].outcome in ("success", "lost_target", "timeout", "crash")
        and len(res[0].commands) > 3
    )
    with pytest.raises(UsageError, match="config.json"):
        (tmp_path / "empty").mkdir()
        cli._policy_factory(str(tmp_path / "empty"))
