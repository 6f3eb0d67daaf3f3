"""An exported drone policy (``.onnx``) behind the protocol's ``reset`` / ``act``, flown
through the real-time runner, and the real-time server that flies one over ZeroMQ.

    policy = load_onnx_policy("cfc.onnx")         # kind drone_policy, onnxruntime, no torch
    policy.reset()
    command = policy.act(frame, dt)                # uint8 [H, W, 3] -> [4] m/s, rad/s

    serve("cfc.onnx", rate_hz=10)    # flymimic drone serve --policy cfc.onnx --rate 10

:class:`OnnxDronePolicy` gives the commands of the ``LearnedPolicy`` it was exported from
(to float32 rounding): the resize, the CNN head and the de-normalisation are in the graph.
:class:`RealtimeDronePolicy` is the same policy run by the two-thread real-time runner that
:func:`serve` runs (``deploy.realtime.LockstepRunner``: in process, no sockets): each ``act``
hands the frame to the runner's receiver and returns the command the runner publishes, and
``realtime_record`` gives the flight's latency and deadline misses.
:class:`OnnxPolicyFactory` is the picklable per-process maker the flight workers take, so
``drone fly --policy FILE.onnx`` flies the simulator through the runner.

:func:`serve` runs the policy in ``flymimic.deploy.realtime.RealtimeRunner``: frames arrive on a
ZeroMQ PULL socket, the newest is acted on at ``rate_hz``, commands leave on a PUSH socket (the
message format is in ``deploy/realtime.py``). :class:`ServedPolicy` is the other end as a
policy: each ``act`` sends the frame and waits for its command, so the simulator can fly
through the served path, one frame in flight at a time.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from flymimic.common.cli import CommandFailed
from flymimic.deploy.realtime import (
    Frame,
    LockstepRunner,
    RealtimeRunner,
    RunStats,
    ZmqClient,
    ZmqCommandSink,
    ZmqFrameSource,
)
from flymimic.deploy.runtime import OnnxPolicy

FRAMES_ENDPOINT = "tcp://127.0.0.1:5555"
COMMANDS_ENDPOINT = "tcp://127.0.0.1:5556"


class OnnxDronePolicy:
    """``reset`` / ``act`` around an exported ``drone_policy`` graph (batch 1)."""

    def __init__(self, path: str | Path, threads: int = 1) -> None:
        self.runtime = OnnxPolicy(path, kind="drone_policy", threads=threads)
        self.feeds_dt = bool(self.runtime.ports("timespan"))

    def reset(self) -> None:
        self.runtime.reset()

    def act(self, frame: np.ndarray, dt: float) -> np.ndarray:
        """frame: uint8 [H, W, 3] at the exported frame size; dt: seconds since the previous
        frame. Returns [4] = vx, vy, vz (m/s), omega_z (rad/s)."""
        inputs: dict[str, Any] = {"frame": np.asarray(frame)[None]}
        if self.feeds_dt:
            inputs["timespan"] = float(dt)
        return self.runtime.step(inputs)["command"][0].astype(np.float64)


def load_onnx_policy(path: str | Path, threads: int = 1) -> OnnxDronePolicy:
    """An exported drone policy; a ValueError naming the file if it is none."""
    return OnnxDronePolicy(path, threads)


class RealtimeDronePolicy:
    """An exported drone policy flown through the real-time runner at ``rate_hz``, in lockstep.

    ``reset`` starts a runner for the flight; ``act`` hands it the frame (the flight's first
    with ``reset``, so the runner zeroes the state as a served policy does) and returns its
    command: the commands are the onnxruntime policy's, and the runner times them. The
    simulator waits for each command, so no frame is dropped and the flight is the one flown
    without the runner, while the latency (tick to command) and the deadline misses are the
    runner's own. ``realtime_record`` ends the flight's run and returns its record.
    """

    def __init__(self, path: str | Path, rate_hz: float, threads: int = 1) -> None:
        self.policy = load_onnx_policy(path, threads)
        self.rate_hz = float(rate_hz)
        self.step = frame_step(self.policy, 1.0 / self.rate_hz)
        self.runner: LockstepRunner | None = None
        self.seq = 0

    def reset(self) -> None:
        if self.runner is not None:
            self.runner.close()
        self.runner = LockstepRunner(self.step, self.rate_hz)
        self.seq = 0

    def act(self, frame: np.ndarray, dt: float) -> np.ndarray:
        if self.runner is None:
            raise RuntimeError("RealtimeDronePolicy.act before reset: no flight is running")
        self.seq += 1
        sent = Frame(self.seq, np.asarray(frame), float(dt), reset=self.seq == 1)
        return np.asarray(self.runner.exchange(sent).values, dtype=np.float64)

    def realtime_record(self) -> dict[str, Any] | None:
        """The flight's run: rate, steps, frames received and dropped, deadline misses, idle
        ticks, median / p99 / max latency and the latency of every step (ms); None before a
        flight."""
        if self.runner is None:
            return None
        stats = self.runner.close()
        self.runner = None
        latencies = [round(1e3 * s, 4) for s in stats.latencies_s]
        return {"rate_hz": self.rate_hz, **stats.summary(), "latencies_ms": latencies}


class OnnxPolicyFactory:
    """Picklable ``factory(seed) -> policy`` for ``drone.eval.protocol.run_flights``; opens the
    file once per process (the runner calls ``reset`` before each flight). ``rate_hz``: fly it
    through the real-time runner at this rate (:class:`RealtimeDronePolicy`); None: call
    onnxruntime directly (:class:`OnnxDronePolicy`)."""

    def __init__(self, path: str | Path, threads: int = 1, rate_hz: float | None = None) -> None:
        self.path = str(path)
        self.threads = threads
        self.rate_hz = rate_hz
        self._policy: OnnxDronePolicy | RealtimeDronePolicy | None = None

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, "_policy": None}

    def __call__(self, seed: int) -> OnnxDronePolicy | RealtimeDronePolicy:
        if self._policy is None:
            if self.rate_hz is None:
                self._policy = load_onnx_policy(self.path, self.threads)
            else:
                self._policy = RealtimeDronePolicy(self.path, self.rate_hz, self.threads)
        return self._policy


def frame_step(policy: Any, period_s: float) -> Any:
    """The runner's ``step(frame)`` for a policy: reset on a flight's first frame, and the
    nominal period for a frame that carries no dt."""

    def step(frame: Frame) -> np.ndarray:
        if frame.reset:
            policy.reset()
        return policy.act(frame.image, period_s if frame.dt is None else frame.dt)

    return step


def serve(
    policy_file: str | Path,
    rate_hz: float,
    frames: str = FRAMES_ENDPOINT,
    commands: str = COMMANDS_ENDPOINT,
    max_steps: int | None = None,
    duration_s: float | None = None,
    threads: int = 1,
) -> RunStats:
    """Serve an exported drone policy: frames in on ``frames`` (bound PULL), commands out on
    ``commands`` (bound PUSH), the newest frame acted on at ``rate_hz``. Runs until a client
    sends the end message, ``max_steps``, ``duration_s`` or Ctrl-C; returns the run's stats."""
    policy = load_onnx_policy(policy_file, threads)
    policy.reset()
    source = ZmqFrameSource(frames)
    sink = ZmqCommandSink(commands)
    runner = RealtimeRunner(frame_step(policy, 1.0 / rate_hz), source, sink, rate_hz)
    try:
        return runner.run(max_steps=max_steps, duration_s=duration_s)
    except KeyboardInterrupt:
        runner.stop()
        return runner.stats
    finally:
        source.close()
        sink.close()


class ServedPolicy:
    """A policy whose commands come from a :func:`serve` process: ``act`` sends the frame and
    waits up to ``timeout_s`` for the command of that frame."""

    def __init__(
        self,
        frames: str = FRAMES_ENDPOINT,
        commands: str = COMMANDS_ENDPOINT,
        timeout_s: float = 10.0,
    ) -> None:
        self.client = ZmqClient(frames, commands)
        self.timeout_s = timeout_s
        self.seq = 0
        self.first = True

    def reset(self) -> None:
        self.first = True

    def act(self, frame: np.ndarray, dt: float) -> np.ndarray:
        self.seq += 1
        self.client.send(Frame(self.seq, np.asarray(frame), float(dt), reset=self.first))
        self.first = False
        while True:
            reply = self.client.receive(self.timeout_s)
            if reply is None:
                raise CommandFailed(f"no command for frame {self.seq} within {self.timeout_s} s")
            if reply["seq"] == self.seq:
                return np.asarray(reply["command"], dtype=np.float64)

    def close(self, end_server: bool = True) -> None:
        if end_server:
            self.client.end()
        self.client.close()
