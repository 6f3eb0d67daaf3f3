import numpy as np
import pytest

from flymimic.drone.eval.openloop import agreement, best_lag, expert_sequences, openloop_report
from flymimic.drone.world.drone_world import WorldConfig


def _signals(n=3, t=80, seed=0):
    rng = np.random.default_rng(seed)
    # smooth random labels, as a yaw rate is
    out = []
    for _ in range(n):
        x = np.cumsum(rng.standard_normal((t, 4)), axis=0)
        out.append(x - x.mean(0))
    return out


def test_identical_outputs_agree_perfectly_at_lag_zero():
    labels = _signals()
    rep = agreement([x.copy() for x in labels], labels)
    assert all(
        rep[c]["corr"] == pytest.approx(1.0) and rep[c]["r2"] == pytest.approx(1.0)
        for c in ("vx", "vy", "vz", "omega_z")
    )
    assert rep["yaw_lag_steps"] == 0


def test_a_delayed_copy_is_found_at_its_delay():
    labels = _signals(t=120)
    delayed = [
        np.concatenate([np.repeat(x[:1], 6, 0), x[:-6]]) for x in labels
    ]  # output[t] = label[t - 6]
    assert best_lag(delayed, labels, channel=3)[0] == 6
    assert best_lag(delayed, labels, channel=3)[1] == pytest.approx(1.0)
    assert agreement(delayed, labels)["omega_z"]["r2"] < agreement(labels, labels)["omega_z"]["r2"]


def test_predicting_the_mean_scores_r2_zero():
    labels = _signals()
    mean = np.concatenate(labels).mean(0)
    rep = agreement([np.broadcast_to(mean, x.shape).copy() for x in labels], labels)
    assert rep["vx"]["r2"] == pytest.approx(0.0, abs=1e-9) and rep["vx"]["corr"] == 0.0


class _Replay:
    """A policy that answers each frame with the label recorded for it (keyed by the frame)."""

    def __init__(self, sequences):
        self.table = {
            s.frames[i].tobytes(): s.labels[i] for s in sequences for i in range(len(s.frames))
        }

    def reset(self):
        pass

    def act(self, frame, dt):
        return self.table[np.asarray(frame).tobytes()]


@pytest.mark.slow
def test_expert_sequences_pair_each_frame_with_its_label_and_the_replay_agrees():
    seqs = expert_sequences(
        "training_woods", flights=3, seconds=1.0, world_config=WorldConfig(renderer="tiny")
    )
    assert [s.slot for s in seqs] == ["left", "centre", "right"]
    for s in seqs:
        assert s.frames.dtype == np.uint8 and len(s.frames) == len(s.labels) == len(s.dt) == 10
    # the left start turns left (counter-clockwise, positive), the right one right
    assert seqs[0].labels[-1, 3] > 0.05 and seqs[2].labels[-1, 3] < -0.05
    rep = openloop_report(_Replay(seqs), seqs)
    assert rep["omega_z"]["r2"] == pytest.approx(1.0) and rep["yaw_lag_steps"] == 0


@pytest.mark.slow
def test_command_labels_lead_the_measured_ones():
    cfg = WorldConfig(renderer="tiny")
    imu = expert_sequences("training_woods", flights=1, seconds=2.0, world_config=cfg)[0]
    cmd = expert_sequences(
        "training_woods", flights=1, seconds=2.0, world_config=cfg, labels="command"
    )[0]
    assert np.array_equal(imu.frames, cmd.frames)  # the same flight
    # the flight controller's first-order lag: the measured yaw rate follows the command late
    assert best_lag([imu.labels], [cmd.labels], channel=3)[0] >= 1
    with pytest.raises(ValueError, match="labels"):
        expert_sequences("training_woods", flights=1, seconds=1.0, world_config=cfg, labels="stick")
