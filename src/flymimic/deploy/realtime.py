"""A real-time policy runner: the newest frame in, a command out at a fixed rate.

Two threads, as the thesis's onboard node runs them:

* the **receiver** takes frames from a :class:`FrameSource` as they come and puts each in a
  one-slot :class:`Mailbox`; a frame not yet read when the next arrives is dropped, never
  queued, so the policy never acts on a stale frame;
* the **controller** ticks at ``rate_hz``: at each tick it takes the newest frame (if a new
  one came), runs the policy and hands the command to a :class:`CommandSink`. A step that ends
  after its tick's deadline (tick + 1 / rate) is a deadline miss; the ticks it overran are
  skipped, not caught up.

:class:`RunStats` records per-step latency (tick to command sent), frames received and dropped,
deadline misses and idle ticks (no new frame). The clock and the sleep are parameters, so a
test drives the controller with a fake clock.

Transports are pluggable: in process (:class:`CallableSource`, :class:`CallableSink`; and
:class:`LockstepRunner`, a runner in a background thread that a caller in the same process
hands one frame at a time and waits for its command, as a simulator does) and ZeroMQ
(:class:`ZmqFrameSource`, :class:`ZmqCommandSink`). ZeroMQ (pyzmq) because it is brokerless
(two processes connect directly, nothing else to run), needs no ROS installation (ROS is not
on PyPI), and has bindings for C, C++ and Rust, the languages of robot software,
so a camera driver or flight controller speaks to the runner without Python. Messages:

    frame   (client -> runner, PUSH -> PULL): multipart [header, pixels]
            header = JSON {"seq": int, "shape": [H, W, 3], "dtype": "uint8",
                           "dt": seconds since the previous frame, "reset": bool}
            pixels = the raw C-order bytes of the image
    command (runner -> client, PUSH -> PULL): JSON {"seq": the frame's seq,
            "command": [vx, vy, vz, omega_z], "latency_s": float, "missed": bool}

This module imports numpy (and pyzmq for its transport) only: no torch, no onnxruntime.
"""

from __future__ import annotations

import json
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np


@dataclass
class Frame:
    """One camera frame as the runner receives it."""

    seq: int
    image: np.ndarray
    dt: float | None = None  # seconds since the previous frame (None: the nominal period)
    reset: bool = False  # the first frame of a flight: zero the policy's state first


@dataclass
class Command:
    seq: int  # the frame's
    values: np.ndarray
    latency_s: float  # from the tick to the command handed to the sink
    missed: bool  # the step ended after its deadline


@dataclass
class RunStats:
    steps: int = 0
    frames_received: int = 0
    frames_dropped: int = 0
    deadline_misses: int = 0
    idle_ticks: int = 0
    latencies_s: list[float] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        lat = np.asarray(self.latencies_s) * 1e3
        quantiles = (
            {
                "latency_median_ms": float(np.median(lat)),
                "latency_p99_ms": float(np.quantile(lat, 0.99)),
                "latency_max_ms": float(lat.max()),
            }
            if lat.size
            else {}
        )
        counts = {k: int(v) for k, v in vars(self).items() if k != "latencies_s"}
        return {**counts, **quantiles}


class Mailbox:
    """One slot: ``put`` replaces an unread item (and says so), ``take`` empties the slot."""

    def __init__(self) -> None:
        self._item: Any = None
        self._full = False
        self._lock = threading.Lock()

    def put(self, item: Any) -> bool:
        """Store ``item``; True when an unread one was dropped to make room."""
        with self._lock:
            dropped = self._full
            self._item, self._full = item, True
            return dropped

    def take(self) -> Any:
        """The newest unread item, or None."""
        with self._lock:
            item, self._item, self._full = self._item, None, False
            return item


class FrameSource(Protocol):
    def receive(self, timeout_s: float) -> Frame | None:
        """The next frame, or None if none came within ``timeout_s``; raise
        :class:`EndOfFrames` when there will be no more."""


class CommandSink(Protocol):
    def send(self, command: Command) -> None: ...


class EndOfFrames(Exception):
    """A source has no more frames."""


class CallableSource:
    """In process: ``fn()`` returns the next Frame, None (nothing yet) or raises EndOfFrames."""

    def __init__(self, fn: Callable[[], Frame | None]) -> None:
        self.fn = fn

    def receive(self, timeout_s: float) -> Frame | None:
        return self.fn()


class CallableSink:
    """In process: every command goes to ``fn(command)``."""

    def __init__(self, fn: Callable[[Command], None]) -> None:
        self.fn = fn

    def send(self, command: Command) -> None:
        self.fn(command)


class RealtimeRunner:
    """Run ``step(frame) -> command values`` on the newest frame at ``rate_hz``.

    ``run`` starts the receiver thread, runs the controller in the calling thread and returns
    its :class:`RunStats` after ``max_steps`` steps, ``duration_s`` seconds, :meth:`stop`, or
    once the source has ended and its last frame was acted on.
    """

    def __init__(
        self,
        step: Callable[[Frame], np.ndarray],
        source: FrameSource,
        sink: CommandSink,
        rate_hz: float,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        poll_s: float = 0.01,
    ) -> None:
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        self.step, self.source, self.sink = step, source, sink
        self.period = 1.0 / rate_hz
        self.clock, self.sleep, self.poll_s = clock, sleep, poll_s
        self.mailbox = Mailbox()
        self.stats = RunStats()
        self._stop = threading.Event()
        self._ended = threading.Event()

    def stop(self) -> None:
        self._stop.set()

    def run(self, max_steps: int | None = None, duration_s: float | None = None) -> RunStats:
        receiver = threading.Thread(target=self._receive, name="frame-receiver", daemon=True)
        receiver.start()
        try:
            self._control(max_steps, duration_s)
        finally:
            self._stop.set()
            receiver.join()
        return self.stats

    def _receive(self) -> None:
        while not self._stop.is_set():
            try:
                frame = self.source.receive(self.poll_s)
            except EndOfFrames:
                self._ended.set()
                return
            if frame is not None:
                self.stats.frames_received += 1
                self.stats.frames_dropped += self.mailbox.put(frame)

    def _control(self, max_steps: int | None, duration_s: float | None) -> None:
        tick = self.clock()
        end = None if duration_s is None else tick + duration_s
        while not self._stop.is_set():
            if max_steps is not None and self.stats.steps >= max_steps:
                return
            if end is not None and tick >= end:
                return
            ended = self._ended.is_set()  # before take: the source's last put came before it
            frame = self.mailbox.take()
            if frame is None:
                if ended:
                    return
                self.stats.idle_ticks += 1
            else:
                self._act(frame, tick)
            tick = self._next_tick(tick)

    def _act(self, frame: Frame, tick: float) -> None:
        values = np.asarray(self.step(frame))
        now = self.clock()
        missed = bool(now > tick + self.period)
        self.sink.send(Command(frame.seq, values, now - tick, missed))
        self.stats.steps += 1
        self.stats.deadline_misses += missed
        self.stats.latencies_s.append(now - tick)

    def _next_tick(self, tick: float) -> float:
        """The next tick not yet past: ticks a late step overran are skipped."""
        following = tick + self.period
        now = self.clock()
        if now > following:
            following += math.ceil((now - following) / self.period) * self.period
        self.sleep(max(0.0, following - self.clock()))
        return following


# ----------------------------------------------------------------------------- in process, lockstep
_END = object()  # LockstepRunner's frame queue: no more frames


class LockstepRunner:
    """A :class:`RealtimeRunner` in a background thread, fed one frame at a time.

    ``exchange(frame)`` hands the frame to the runner's receiver and returns the command the
    runner publishes for it, so a caller that waits for each command (a simulator, whose time
    stops while the policy thinks) has at most one frame in flight. The runner's protocol is
    unchanged: the frame waits in the mailbox for the next tick, the step's latency is timed
    from that tick, a step past its deadline is a miss, and the ticks at which the caller had
    no frame ready (it was simulating) are idle ticks.

    An error the step raises (a frame of the wrong shape) ends the runner and is raised again
    by ``exchange`` in the caller's thread. ``close`` ends the run and returns its stats.
    """

    def __init__(
        self,
        step: Callable[[Frame], np.ndarray],
        rate_hz: float,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self._frames: queue.Queue[Any] = queue.Queue()
        self._commands: queue.Queue[Command | None] = queue.Queue()
        self.runner = RealtimeRunner(step, self, self, rate_hz, clock, sleep)
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="lockstep-runner", daemon=True)
        self._thread.start()

    @property
    def stats(self) -> RunStats:
        return self.runner.stats

    def _run(self) -> None:
        try:
            self.runner.run()
        except BaseException as err:  # noqa: BLE001  handed to the caller's thread
            self.error = err
        finally:
            self._commands.put(None)  # wakes an exchange waiting on a runner that has ended

    def receive(self, timeout_s: float) -> Frame | None:
        """The runner's FrameSource: the caller's next frame, waiting up to ``timeout_s``."""
        try:
            frame = self._frames.get(timeout=timeout_s)
        except queue.Empty:
            return None
        if frame is _END:
            raise EndOfFrames
        return frame

    def send(self, command: Command) -> None:
        """The runner's CommandSink."""
        self._commands.put(command)

    def exchange(self, frame: Frame) -> Command:
        """Hand ``frame`` to the runner; its command (raises what the step raised)."""
        if self.error is not None:
            raise self.error
        if not self._thread.is_alive():
            raise RuntimeError("the real-time runner has ended; no frame can be acted on")
        self._frames.put(frame)
        while True:
            command = self._commands.get()
            if command is None:
                if self.error is not None:
                    raise self.error
                raise RuntimeError(f"the real-time runner ended before frame {frame.seq}")
            if command.seq == frame.seq:
                return command

    def close(self) -> RunStats:
        """End the run (after the frame in flight, if any) and return its stats."""
        self._frames.put(_END)
        self._thread.join()
        return self.stats


# ----------------------------------------------------------------------------- ZeroMQ
END = b"end"  # a one-part message: the client has no more frames


def encode_frame(frame: Frame) -> list[bytes]:
    """The two parts of a frame message (see the module docstring)."""
    image = np.ascontiguousarray(frame.image)
    header = {
        "seq": int(frame.seq),
        "shape": list(image.shape),
        "dtype": image.dtype.name,
        "dt": None if frame.dt is None else float(frame.dt),
        "reset": bool(frame.reset),
    }
    return [json.dumps(header).encode(), image.tobytes()]


def decode_frame(parts: list[bytes]) -> Frame:
    header = json.loads(parts[0])
    image = np.frombuffer(parts[1], dtype=np.dtype(header["dtype"])).reshape(header["shape"])
    return Frame(header["seq"], image, header.get("dt"), bool(header.get("reset", False)))


class ZmqFrameSource:
    """Frames from a ZeroMQ PULL socket (bound at ``endpoint`` unless ``bind`` is False)."""

    def __init__(self, endpoint: str, bind: bool = True, context: Any = None) -> None:
        import zmq

        self.context = context or zmq.Context.instance()
        self.socket = self.context.socket(zmq.PULL)
        self.socket.setsockopt(zmq.LINGER, 0)
        self.socket.bind(endpoint) if bind else self.socket.connect(endpoint)

    def receive(self, timeout_s: float) -> Frame | None:
        if not self.socket.poll(int(timeout_s * 1000)):
            return None
        parts = self.socket.recv_multipart()
        if parts == [END]:
            raise EndOfFrames
        return decode_frame(parts)

    def close(self) -> None:
        self.socket.close()


class ZmqCommandSink:
    """Commands to a ZeroMQ PUSH socket; a command no peer can take now is dropped, counted."""

    def __init__(self, endpoint: str, bind: bool = True, context: Any = None) -> None:
        import zmq

        self.context = context or zmq.Context.instance()
        self.socket = self.context.socket(zmq.PUSH)
        self.socket.setsockopt(zmq.LINGER, 0)
        self.socket.bind(endpoint) if bind else self.socket.connect(endpoint)
        self.dropped = 0

    def send(self, command: Command) -> None:
        import zmq

        message = {
            "seq": int(command.seq),
            "command": [float(v) for v in np.ravel(command.values)],
            "latency_s": float(command.latency_s),
            "missed": bool(command.missed),
        }
        try:
            self.socket.send_json(message, flags=zmq.NOBLOCK)
        except zmq.Again:
            self.dropped += 1

    def close(self) -> None:
        self.socket.close()


class ZmqClient:
    """The other end (a camera driver, a simulator): PUSH frames, PULL commands."""

    def __init__(self, frames: str, commands: str, context: Any = None) -> None:
        import zmq

        self.context = context or zmq.Context.instance()
        self.frames = self.context.socket(zmq.PUSH)
        self.commands = self.context.socket(zmq.PULL)
        for s in (self.frames, self.commands):
            s.setsockopt(zmq.LINGER, 0)
        self.frames.connect(frames)
        self.commands.connect(commands)

    def send(self, frame: Frame) -> None:
        self.frames.send_multipart(encode_frame(frame))

    def receive(self, timeout_s: float) -> dict[str, Any] | None:
        if not self.commands.poll(int(timeout_s * 1000)):
            return None
        return self.commands.recv_json()

    def end(self) -> None:
        self.frames.send(END)

    def close(self) -> None:
        self.frames.close()
        self.commands.close()
