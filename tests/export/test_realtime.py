"""The real-time runner acts on the newest frame, drops late ones and counts deadline misses."""

import threading

import numpy as np
import pytest

from flymimic.deploy.realtime import (
    CallableSink,
    CallableSource,
    EndOfFrames,
    Frame,
    LockstepRunner,
    Mailbox,
    RealtimeRunner,
    ZmqClient,
    ZmqCommandSink,
    ZmqFrameSource,
)


def test_mailbox_keeps_only_the_newest_item():
    box = Mailbox()
    assert box.put(1) is False
    assert box.put(2) is True  # 1 was never read: dropped
    assert box.take() == 2
    assert box.take() is None


def test_frames_that_arrive_while_the_policy_is_busy_are_dropped_not_queued():
    started, release = threading.Event(), threading.Event()
    frames = iter(range(6))
    calls = {"n": 0}

    def source():
        calls["n"] += 1
        if calls["n"] == 2:
            started.wait(5)  # frames 1-5 arrive only once the policy is busy with frame 0
        if calls["n"] == 7:
            release.set()  # frame 5 is in the mailbox: let the policy finish frame 0
            raise EndOfFrames
        seq = next(frames)
        return Frame(seq, np.full((2, 2, 3), seq, np.uint8))

    def slow_policy(frame):
        if frame.seq == 0:
            started.set()
            release.wait(5)
        return np.array([frame.seq, 0, 0, 0], float)

    acted = []
    runner = RealtimeRunner(
        slow_policy, CallableSource(source), CallableSink(acted.append), rate_hz=1000
    )
    stats = runner.run()
    assert [c.seq for c in acted] == [0, 5]  # the newest frame, never the queue 1..5
    assert stats.frames_received == 6 and stats.frames_dropped == 4 and stats.steps == 2


class FakeClock:
    """Time that moves only when the runner sleeps or the policy works."""

    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now

    def sleep(self, seconds):
        self.now += seconds


def test_a_step_longer_than_the_period_is_a_deadline_miss_and_its_ticks_are_skipped():
    clock, period = FakeClock(), 0.1
    ticks = []

    def late_policy(frame):
        ticks.append(clock.now)
        clock.now += 1.5 * period  # every step overruns its deadline
        return np.zeros(4)

    seq = iter(range(10**6))
    source = CallableSource(lambda: Frame(next(seq), np.zeros((2, 2, 3), np.uint8)))
    runner = RealtimeRunner(
        late_policy, source, CallableSink(lambda c: None), 1 / period, clock, clock.sleep
    )
    stats = runner.run(max_steps=3)
    assert stats.steps == 3 and stats.deadline_misses == 3
    assert np.allclose(stats.latencies_s, 1.5 * period)
    # a 1.5-period step skips the tick it overran: steps start at least two periods apart
    assert all(b - a >= 2 * period - 1e-9 for a, b in zip(ticks, ticks[1:], strict=False))


def test_zeromq_round_trip_of_frames_and_commands(tmp_path):
    frames, commands = f"ipc://{tmp_path}/frames", f"ipc://{tmp_path}/commands"
    source, sink = ZmqFrameSource(frames), ZmqCommandSink(commands)
    client = ZmqClient(frames, commands)

    def policy(frame):
        return np.array([frame.image.mean(), frame.dt, float(frame.reset), 0.0])

    runner = RealtimeRunner(policy, source, sink, rate_hz=500)
    thread = threading.Thread(target=runner.run)
    thread.start()
    replies = []
    for seq in range(3):
        client.send(Frame(seq, np.full((4, 6, 3), seq, np.uint8), dt=0.05, reset=seq == 0))
        replies.append(client.receive(5.0))
    client.end()
    thread.join(5)
    for c in (source, sink, client):
        c.close()
    assert [r["seq"] for r in replies] == [0, 1, 2]
    assert [r["command"][:3] for r in replies] == [[0, 0.05, 1], [1, 0.05, 0], [2, 0.05, 0]]
    assert not thread.is_alive()


def test_lockstep_hands_each_frame_to_the_runner_and_returns_its_command():
    acted = []

    def policy(frame):
        acted.append(threading.current_thread().name)
        return np.array([frame.seq, frame.image.sum(), frame.dt, float(frame.reset)])

    runner = LockstepRunner(policy, rate_hz=1000)
    commands = [
        runner.exchange(Frame(k, np.full((2, 2, 3), k, np.uint8), 0.1, reset=k == 0))
        for k in range(5)
    ]
    stats = runner.close()
    assert [c.values.tolist() for c in commands] == [
        [k, 12 * k, 0.1, float(k == 0)] for k in range(5)
    ]
    assert set(acted) == {"lockstep-runner"}  # the runner's controller ran every step
    assert stats.steps == stats.frames_received == 5 and stats.frames_dropped == 0
    assert len(stats.latencies_s) == 5  # every step timed; misses are the machine's: not asserted


def test_an_error_of_the_step_is_raised_in_the_callers_thread():
    def policy(frame):
        raise ValueError(f"frame {frame.seq}: expected uint8")

    runner = LockstepRunner(policy, rate_hz=1000)
    for _ in range(2):  # and again: the runner has ended, the error stays
        with pytest.raises(ValueError, match="frame 1: expected uint8"):
            runner.exchange(Frame(1, np.zeros((2, 2, 3), np.uint8)))
    assert runner.close().steps == 0
