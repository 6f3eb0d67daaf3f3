import numpy as np
import pytest

from flymimic.drone.world.dynamics import DroneState, DynamicsConfig, Gusts, clip_command, step


def _fly(cmd, seconds, cfg, dt=0.1, state=None):
    s = state or DroneState(position=np.array([0.0, 0.0, 2.0]))
    for _ in range(int(round(seconds / dt))):
        s = step(s, np.asarray(cmd, float), dt, cfg)
    return s


def test_constant_command_from_rest_matches_first_order_lag_solution():
    cfg = DynamicsConfig(tau_v=0.4)
    u = np.array([1.5, -0.5, 0.3, 0.0])
    t = 4.0
    s = _fly(u, t, cfg)
    # x(t) = u (t - tau (1 - exp(-t / tau))) per channel, from rest, yaw fixed at 0
    travelled = u[:3] * (t - cfg.tau_v * (1 - np.exp(-t / cfg.tau_v)))
    np.testing.assert_allclose(s.position, np.array([0, 0, 2.0]) + travelled, atol=1e-9)
    np.testing.assert_allclose(s.velocity, u[:3] * (1 - np.exp(-t / cfg.tau_v)), atol=1e-12)


def test_constant_yaw_rate_integrates_to_analytic_heading():
    cfg = DynamicsConfig(tau_yaw=0.25)
    s = _fly([0, 0, 0, 0.5], 2.0, cfg)
    expected = 0.5 * (2.0 - 0.25 * (1 - np.exp(-2.0 / 0.25)))
    assert s.yaw == pytest.approx(expected, abs=1e-9)


def test_steady_forward_speed_and_yaw_rate_fly_a_circle_of_radius_v_over_omega():
    cfg = DynamicsConfig(substeps=20)
    v, w = 2.0, 0.5
    s0 = DroneState(position=np.zeros(3), yaw=0.0, velocity=np.array([v, 0, 0]), yaw_rate=w)
    t = 6.0
    s = _fly([v, 0, 0, w], t, cfg, state=s0)
    # from the origin heading +x, turning left on a circle of radius R centred at (0, R)
    r = v / w
    np.testing.assert_allclose(
        s.position[:2], [r * np.sin(w * t), r * (1 - np.cos(w * t))], atol=2e-3
    )
    assert s.yaw == pytest.approx(np.arctan2(np.sin(w * t), np.cos(w * t)))


def test_body_frame_forward_follows_heading():
    cfg = DynamicsConfig()
    s0 = DroneState(position=np.zeros(3), yaw=np.pi / 2, velocity=np.array([1.0, 0, 0]))
    s = step(s0, np.array([1.0, 0, 0, 0]), 1.0, cfg)
    np.testing.assert_allclose(s.position, [0.0, 1.0, 0.0], atol=1e-9)


def test_commands_are_clipped_to_limits():
    cfg = DynamicsConfig(max_speed=3.0, max_climb=1.5, max_yaw_rate=1.2)
    np.testing.assert_allclose(clip_command(np.array([10, -10, 5, -3.0]), cfg), [3, -3, 1.5, -1.2])


def test_ground_stops_descent():
    s = _fly([0, 0, -1.5, 0], 5.0, DynamicsConfig())
    assert s.position[2] == pytest.approx(0.0)


def test_gusts_have_the_stationary_standard_deviation():
    g = Gusts(0.3, 2.0, (0.0, 0.0), np.random.default_rng(0))
    xs = np.array([g.step(0.1) for _ in range(20000)])
    assert xs[:, 0].std() == pytest.approx(0.3, rel=0.15)
    assert abs(xs[:, 0].mean()) < 0.08
