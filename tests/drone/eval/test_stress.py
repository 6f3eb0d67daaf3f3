import json

import numpy as np
import pytest
import torch

from flymimic.drone.data.augment import photometric
from flymimic.drone.data.recording import write_run
from flymimic.drone.eval.stress import (
    THESIS_SEVERITIES,
    integrate_path,
    perturb,
    perturbed_batch,
    severity_key,
    stress_figure,
    stress_test,
)
from flymimic.drone.policies.learned import LearnedPolicy, pixel_policy_model
from flymimic.drone.world.dynamics import DroneState, DynamicsConfig, step

H, W = 64, 72  # the CNN head needs at least 61x61


def frames(t: int = 3, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (t, H, W, 3), dtype=np.uint8)


@pytest.fixture(scope="module")
def policies():
    torch.manual_seed(0)
    return {
        "cfc": LearnedPolicy(pixel_policy_model("cfc", H, W, units=8)),
        "lstm": LearnedPolicy(pixel_policy_model("lstm", H, W, units=8)),
    }


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    rng = np.random.default_rng(0)
    out = []
    for i in range(2):
        n = 10
        base = np.linspace(40, 200, W)[None, None, :, None] * rng.uniform(0.5, 1.0, (1, 1, 1, 3))
        f = np.clip(base + rng.normal(0, 20, (n, H, W, 3)), 0, 255).astype(np.uint8)
        times = np.cumsum(np.full(n, 0.1)) if i == 0 else None  # one run with a time column
        out.append(write_run(root / f"run_{i}", f, np.zeros((n, 4)), times=times))
    return out


# ---------------------------------------------------------------- integration


def test_constant_turn_is_a_circle_of_radius_v_over_w_with_first_order_error():
    v, w, duration = 2.0, 0.5, 4.0
    errors = []
    for dt in (0.01, 0.005, 0.0025):
        n = round(duration / dt)
        p, yaw = integrate_path(np.tile([v, 0.0, 0.0, w], (n, 1)), dt)
        t = np.arange(n + 1) * dt
        exact = np.stack(
            [v / w * np.sin(w * t), v / w * (1 - np.cos(w * t)), np.zeros_like(t)], axis=-1
        )
        np.testing.assert_allclose(yaw, w * t, atol=1e-12)
        errors.append(np.abs(p - exact).max())
    assert errors[0] < 0.05
    # forward Euler: halving dt halves the error
    np.testing.assert_allclose(np.array(errors[:-1]) / np.array(errors[1:]), 2.0, rtol=0.05)


def test_forward_flight_is_a_straight_line_at_the_initial_heading():
    yaw0 = 0.7
    p, yaw = integrate_path(
        np.tile([1.5, 0.0, 0.0, 0.0], (20, 1)), 0.1, yaw0=yaw0, position0=[1.0, 2.0, 3.0]
    )
    s = np.arange(21) * 0.15
    expected = np.stack([1.0 + s * np.cos(yaw0), 2.0 + s * np.sin(yaw0), np.full(21, 3.0)], axis=-1)
    np.testing.assert_allclose(p, expected, atol=1e-12)
    np.testing.assert_allclose(yaw, yaw0)


def test_lateral_and_vertical_commands_follow_the_dynamics_convention():
    # vy is left: at yaw 0 it moves +y, at yaw pi/2 it moves -x; vz is up
    p, _ = integrate_path([[0.0, 1.0, 0.0, 0.0]], 1.0)
    np.testing.assert_allclose(p[-1], [0.0, 1.0, 0.0], atol=1e-12)
    p, _ = integrate_path([[0.0, 1.0, 0.0, 0.0]], 1.0, yaw0=np.pi / 2)
    np.testing.assert_allclose(p[-1], [-1.0, 0.0, 0.0], atol=1e-12)
    p, _ = integrate_path([[0.0, 0.0, 0.5, 0.0]], 2.0)
    np.testing.assert_allclose(p[-1], [0.0, 0.0, 1.0], atol=1e-12)
    # and the simulator's dynamics agree (instant response, no turning)
    cfg = DynamicsConfig(tau_v=1e-6, tau_yaw=1e-6, substeps=1)
    s = step(DroneState(yaw=np.pi / 2), np.array([0.5, 1.0, 0.3, 0.0]), 1.0, cfg)
    p, _ = integrate_path([[0.5, 1.0, 0.3, 0.0]], 1.0, yaw0=np.pi / 2)
    np.testing.assert_allclose(p[-1], s.position, atol=1e-5)


def test_integrate_path_batches_over_leading_dims():
    rng = np.random.default_rng(0)
    u, dts = rng.normal(size=(3, 7, 4)), rng.uniform(0.05, 0.2, 7)
    p, yaw = integrate_path(u, dts, yaw0=0.3)
    assert p.shape == (3, 8, 3) and yaw.shape == (3, 8)
    for b in range(3):
        pb, yb = integrate_path(u[b], dts, yaw0=0.3)
        np.testing.assert_allclose(p[b], pb)
        np.testing.assert_allclose(yaw[b], yb)


# ---------------------------------------------------------------- perturbations


def test_noise_is_seeded_and_streams_frame_by_frame():
    x = frames(4)
    a, b = perturb(x, "noise", 30, seed=1), perturb(x, "noise", 30, seed=1)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, perturb(x, "noise", 30, seed=2))
    noise = a - x
    assert abs(noise.std() - 30) < 1.0 and abs(noise.mean()) < 1.0  # std in pixel levels, unclipped
    rng = np.random.default_rng(1)
    np.testing.assert_array_equal(
        np.concatenate([perturb(x[t : t + 1], "noise", 30, rng) for t in range(4)]), a
    )


@pytest.mark.parametrize(
    "kind,severity",
    [
        ("brightness", 0.3),
        ("contrast", 0.5),
        ("contrast", 2.5),
        ("saturation", 0.5),
        ("saturation", 3.25),
    ],
)
def test_photometric_kinds_match_photometric(kind, severity):
    x = frames(2)
    params = {"brightness": 0.0, "contrast": 1.0, "saturation": 1.0, kind: severity}
    expected = photometric(torch.from_numpy(x).float() / 255, **params) * 255
    out = perturb(x, kind, severity, seed=5)
    assert out.dtype == np.float32 and out.shape == x.shape
    np.testing.assert_allclose(out, expected.numpy(), atol=1e-3)
    np.testing.assert_array_equal(out, perturb(x, kind, severity, seed=6))  # no randomness


def test_severities_mean_what_figure_5_1_says():
    grey = np.full((1, 2, 2, 3), 100, dtype=np.uint8)
    # brightness is x times the maximum pixel value
    np.testing.assert_allclose(perturb(grey, "brightness", 0.2, 0), 100 + 0.2 * 255, rtol=1e-6)
    img = np.array([[[[50, 50, 50], [150, 150, 150]]]], dtype=np.uint8)  # frame mean 100
    np.testing.assert_allclose(perturb(img, "contrast", 0.5, 0)[0, 0, :, 0], [75, 125], rtol=1e-5)
    red = np.array([[[[200, 100, 100]]]], dtype=np.uint8)  # V = 200, S = 0.5
    np.testing.assert_allclose(
        perturb(red, "saturation", 0.5, 0)[0, 0, 0], [200, 150, 150], rtol=1e-5
    )


def test_identity_severities_leave_frames_unchanged():
    x = frames(2)
    for kind, sev in [("noise", 0), ("brightness", 0), ("contrast", 1), ("saturation", 1)]:
        np.testing.assert_array_equal(perturb(x, kind, sev, seed=3), x.astype(np.float32))


def test_perturbed_batch_is_each_draw_perturbed_alone():
    x = frames(1, seed=4)
    draws = [("noise", 30.0), ("brightness", 0.3), ("contrast", 1.0), ("contrast", 2.5)]
    draws += [("saturation", 0.5), ("noise", 0.0), ("brightness", -0.2), ("saturation", 3.25)]
    batch = perturbed_batch(x, draws, [np.random.default_rng(i) for i in range(len(draws))])
    assert batch.shape == (1 + len(draws), H, W, 3) and batch.dtype == np.float32
    np.testing.assert_array_equal(batch[0], x[0])
    for i, (kind, sev) in enumerate(draws):
        alone = perturb(x, kind, sev, np.random.default_rng(i))[0]
        np.testing.assert_allclose(batch[1 + i], alone, atol=1e-3)
    with pytest.raises(ValueError, match="factor must be >= 0"):
        perturbed_batch(x, [("saturation", -1.0)], [np.random.default_rng(0)])


def test_perturb_refuses_bad_input():
    with pytest.raises(ValueError, match="unknown kind"):
        perturb(frames(1), "blur", 1.0)
    with pytest.raises(ValueError, match=r"\[T, H, W, 3\]"):
        perturb(frames(1)[0], "noise", 1.0)


# ---------------------------------------------------------------- stress test


def test_identity_severity_gives_zero_divergence(policies, runs):
    sev = {"noise": [0.0], "brightness": [0.0], "contrast": [1.0], "saturation": [1.0]}
    result = stress_test(policies, runs, sev, repeats=2, progress=False)
    for name in policies:
        for kind, (s,) in sev.items():
            # not exactly 0: rows of one batch agree only to float rounding
            assert result[name][kind][severity_key(s)]["mean"] < 1e-6


def test_stress_test_result_shape_and_json(policies, runs, tmp_path):
    sev = {"noise": [15.0, 60.0], "brightness": [0.4], "contrast": [2.5], "saturation": [0.5]}
    result = stress_test(policies, runs, sev, fraction=0.4, repeats=3, seed=0, progress=False)
    again = json.loads(json.dumps(result))
    assert again == result
    assert set(result) == {"cfc", "lstm", "config"}
    assert result["config"]["severities"] == sev
    assert result["config"]["frames_used"] == {str(r): 4 for r in runs}  # 40 % of 10 frames
    for name in policies:
        assert set(result[name]) == set(sev)
        noise = result[name]["noise"]
        assert set(noise) == {"15", "60"}
        assert noise["15"]["runs"] == 2 and noise["15"]["samples"] == 2 * 3
        assert noise["15"]["std"] > 0  # draws differ
        assert noise["60"]["mean"] > noise["15"]["mean"] > 0
        assert result[name]["brightness"]["0.4"]["samples"] == 2  # deterministic: one per run
        for stats in result[name]["contrast"].values():
            assert stats["q25"] <= stats["q75"] and stats["mean"] > 0
    # seeded: the same call gives the same numbers; another seed changes only the noise
    assert stress_test(policies, runs, sev, repeats=3, seed=0, progress=False) == result
    other = stress_test(policies, runs, sev, repeats=3, seed=1, progress=False)
    assert other["cfc"]["noise"] != result["cfc"]["noise"]
    assert other["cfc"]["brightness"] == result["cfc"]["brightness"]

    path = stress_figure(result, tmp_path / "fig" / "stress.png")
    assert path.exists() and path.stat().st_size > 5000


def test_stress_test_divergence_is_the_integrated_command_difference(runs):
    """Against a direct computation: one flight of original frames, one of perturbed."""
    torch.manual_seed(1)
    policy = LearnedPolicy(pixel_policy_model("gru", H, W, units=8))
    result = stress_test({"gru": policy}, runs[:1], {"brightness": [0.3]}, progress=False)
    from flymimic.drone.data.recording import load_run

    rec = load_run(runs[0])
    x, ts = rec.frames[:4], rec.timespans()
    cmds = []
    for f in (x, perturb(x, "brightness", 0.3)):
        policy.reset()
        cmds.append(np.stack([policy.act(f[t], ts[t]) for t in range(4)]))
    p0, _ = integrate_path(cmds[0], ts[1:5])
    p1, _ = integrate_path(cmds[1], ts[1:5])
    np.testing.assert_allclose(
        result["gru"]["brightness"]["0.3"]["mean"], np.linalg.norm(p1[-1] - p0[-1]), rtol=1e-4
    )


def test_policies_fed_side_by_side_score_as_each_alone(policies, runs):
    """Shared sequences go through all policies at once; per-policy lists one at a time: the
    numbers are the same either way."""
    sev = {"noise": [30.0], "contrast": [2.0]}
    together = stress_test(policies, runs, sev, repeats=2, progress=False)
    separate = stress_test(
        policies, {n: list(runs) for n in policies}, sev, repeats=2, progress=False
    )
    for name, policy in policies.items():
        alone = stress_test({name: policy}, runs, sev, repeats=2, progress=False)
        assert together[name] == alone[name] and separate[name] == alone[name]
    assert separate["config"]["runs"] == {n: [str(r) for r in runs] for n in policies}


def test_stress_test_refuses_bad_config(policies, runs):
    with pytest.raises(ValueError, match="unknown perturbation"):
        stress_test(policies, runs, {"blur": [1.0]}, progress=False)
    with pytest.raises(ValueError, match="fraction"):
        stress_test(policies, runs, fraction=0.0, progress=False)
    with pytest.raises(ValueError, match="config"):
        stress_test({"config": policies["cfc"]}, runs, progress=False)


def test_thesis_severities():
    assert THESIS_SEVERITIES == {
        "noise": (15.0, 30.0, 45.0, 60.0),
        "brightness": (0.1, 0.2, 0.3, 0.4),
        "contrast": (0.5, 1.5, 2.0, 2.5),
        "saturation": (0.5, 1.5, 2.5, 3.25),
    }
