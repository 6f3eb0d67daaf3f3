"""The stress test's sequences flown in closed loop by the policies themselves."""

import numpy as np
import pytest

from flymimic.drone.eval.stress import (
    FLIGHT_SEED,
    SCENES,
    closed_loop_sequences,
    severity_key,
    stress_test,
)
from flymimic.drone.learn.dagger import FLIGHT_SEED as DAGGER_SEED
from flymimic.drone.world.camera import CameraConfig
from flymimic.drone.world.drone_world import WorldConfig
from flymimic.drone.world.renderer import make_renderer


@pytest.fixture(scope="module")
def world_config():
    """The GL renderer where EGL works (fast), else pybullet's TinyRenderer; small frames
    (the stub pilots below read no detail, and perturbing them is cheap)."""
    camera = CameraConfig(width=64, height=36)
    try:
        make_renderer(camera, "gl").close()
        return WorldConfig(camera=camera, renderer="gl")
    except RuntimeError:
        return WorldConfig(camera=camera, renderer="tiny")


class TurningPilot:
    """Flies forward while turning at ``turn`` rad/s (the target leaves the view within ~3 s,
    so a flight is short) and keeps every frame it was shown in closed loop. Batches (the
    stress test's) get commands scaled by each frame's brightness, so a perturbation moves
    them."""

    def __init__(self, turn: float) -> None:
        self.turn = turn
        self.flights: list[list[np.ndarray]] = []

    def reset(self) -> None:
        self.flights.append([])

    def act(self, frame, dt):
        f = np.asarray(frame, dtype=np.float64)
        command = np.array([0.5, 0.0, 0.0, self.turn])
        if f.ndim == 3:
            self.flights[-1].append(np.asarray(frame).copy())
            return command
        return command * f.mean(axis=(1, 2, 3))[:, None] / 128.0


def _flown(pilot):
    """The closed-loop flights (the stress test's batches also reset the pilot, with none
    of single frames)."""
    return [f for f in pilot.flights if f]


def test_own_sequences_are_each_policys_own_flights_in_both_scenes(world_config):
    pilots = {"left": TurningPilot(1.0), "right": TurningPilot(-1.0)}
    seqs = closed_loop_sequences(pilots, flights=2, world_config=world_config)
    assert SCENES == ("training_woods", "urban_patio")
    for name, pilot in pilots.items():
        flown = _flown(pilot)
        assert len(seqs[name]) == len(flown) == 2 * 2  # 2 flights in each of 2 scenes
        assert [q.meta["scene"] for q in seqs[name]] == ["training_woods"] * 2 + ["urban_patio"] * 2
        for q, frames in zip(seqs[name], flown, strict=True):
            assert q.meta["flown_by"] == name
            # the first 40 % of what this policy saw in its own flight
            n = len(q.frames)
            assert n == max(1, int(0.4 * q.meta["steps"])) and q.meta["steps"] == len(frames)
            np.testing.assert_array_equal(q.frames, np.stack(frames[:n]))
            assert q.ts.shape == q.hold.shape == (n,)
            np.testing.assert_allclose(q.ts[0], 0.1)  # the nominal period, as fly_one gave it
            np.testing.assert_allclose(q.ts[1:], q.hold[:-1])  # hold_i = t_{i+1} - t_i
    # turning the other way, the other policy saw other frames
    assert not np.array_equal(seqs["left"][0].frames[-1], seqs["right"][0].frames[-1])


def test_flight_seeds_are_outside_the_tables_and_daggers(world_config):
    seqs = closed_loop_sequences({"p": TurningPilot(1.0)}, flights=3, world_config=world_config)
    seeds = {q.meta["seed"] for q in seqs["p"]}
    assert seeds == {FLIGHT_SEED, FLIGHT_SEED + 1, FLIGHT_SEED + 2}
    tables = set(range(20))  # Tables 5.1 / 5.2: seeds 0-19
    dagger = set(range(DAGGER_SEED, DAGGER_SEED + 1000 * 10))  # up to 10 rounds
    assert not seeds & tables and not seeds & dagger
    assert {q.meta["slot"] for q in seqs["p"][:3]} == {"left", "centre", "right"}  # balanced


def test_pooled_sequences_are_flown_in_turn_and_shared_by_every_policy(world_config):
    pilots = {"a": TurningPilot(1.0), "b": TurningPilot(-1.0), "c": TurningPilot(0.8)}
    seqs = closed_loop_sequences(pilots, flights=2, source="pooled", world_config=world_config)
    flyers = [q.meta["flown_by"] for q in seqs["a"]]
    assert flyers == ["a", "b", "c", "a"]  # flight k of scene j: policy (2 j + k) mod 3
    assert seqs["a"] is seqs["b"] is seqs["c"]
    assert [len(_flown(p)) for p in pilots.values()] == [2, 1, 1]
    by_b = seqs["a"][1]
    np.testing.assert_array_equal(by_b.frames, np.stack(_flown(pilots["b"])[0])[: len(by_b.frames)])


def test_stress_test_on_own_sequences_reports_each_policys_runs(world_config):
    pilots = {"left": TurningPilot(1.0), "right": TurningPilot(-1.0)}
    seqs = closed_loop_sequences(
        pilots, scenes=("urban_patio",), flights=2, world_config=world_config
    )
    sev = {"noise": [30.0], "brightness": [0.3]}
    result = stress_test(pilots, seqs, sev, repeats=2, progress=False)
    runs = result["config"]["runs"]
    assert set(runs) == {"left", "right"}
    assert runs["left"] == ["urban_patio/40000 (left)", "urban_patio/40001 (left)"]
    assert result["config"]["frames_used"]["right"] == {
        q.name: len(q.frames) for q in seqs["right"]
    }
    assert [q["flown_by"] for q in result["config"]["sequences"]["right"]] == ["right", "right"]
    for name in pilots:
        stats = result[name]["brightness"][severity_key(0.3)]
        assert stats["runs"] == 2 and stats["samples"] == 2 and stats["mean"] > 0
        assert result[name]["noise"]["30"]["samples"] == 2 * 2


def test_closed_loop_sequences_refuse_an_unknown_source():
    with pytest.raises(ValueError, match="unknown source"):
        closed_loop_sequences({"p": TurningPilot(1.0)}, source="theirs")
