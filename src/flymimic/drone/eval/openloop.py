"""Open-loop agreement: a learned policy's commands on the expert's own protocol flights.

The closed-loop tables say whether a policy flies; this says why one does not. The expert
flies the protocol's starts (``start_pose``: 10 m, left / centre / right) while its frames and
the labels a recording would store (the IMU-like measured velocities, ``DroneState.measured``)
are kept; the policy then runs over those frames as in flight (``reset``, then ``act`` frame
by frame), and its commands are compared with the labels channel by channel:

    corr    Pearson correlation of policy output and label
    r2      1 - MSE / Var(label): 0 is "predict the mean", negative is worse than that
    lag     the delay k (steps) at which corr(policy[t], label[t - k]) is largest, for the yaw
            rate: a policy that copies the drone's own recent rotation — visible as optical
            flow in the frames — instead of reacting to where the target is shows up here as
            a lag of several steps (the "copycat" failure of behaviour cloning with history,
            de Haan et al. 2019, Wen et al. 2020); in closed loop it keeps turning past the target.

These are labels of flights the policy did not steer, so they say nothing about compounding
error; a policy can agree well here and still drift off in closed loop, but one that agrees
poorly or late will not fly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flymimic.drone.eval.protocol import FlightSpec, ProtocolConfig, balanced_flights, start_pose
from flymimic.drone.policies.base import Policy, truth_of
from flymimic.drone.policies.expert import ExpertPilot
from flymimic.drone.policies.learned import OUTPUTS
from flymimic.drone.world.drone_world import LABEL_SOURCES, DroneWorld, WorldConfig, frame_label

CHANNELS = ("vx", "vy", "vz", "omega_z")


@dataclass
class ExpertSequence:
    frames: np.ndarray  # uint8 [T, H, W, 3]: what the drone saw before each command
    labels: np.ndarray  # [T, 4] what a recording labels the frame with (measured motion or command)
    dt: np.ndarray  # [T] seconds before each frame's command
    slot: str


def expert_sequences(
    env: str,
    flights: int = 6,
    seconds: float = 8.0,
    seed: int = 5000,
    world_config: WorldConfig | None = None,
    protocol: ProtocolConfig | None = None,
    labels: str = "imu",
) -> list[ExpertSequence]:
    """The expert's first ``seconds`` of ``flights`` balanced protocol flights in ``env``
    (flight i has seed ``seed + i``; the default seeds are not the benchmark's flight seeds),
    labelled as ``collect_run`` labels with ``labels`` ("imu" or "command")."""
    if labels not in LABEL_SOURCES:
        raise ValueError(f"labels: expected one of {LABEL_SOURCES}, got {labels!r}")
    cfg = protocol or ProtocolConfig()
    world = DroneWorld(env, world_config)
    out = []
    try:
        steps = max(2, int(round(seconds * world.config.control_hz)))
        for flight in balanced_flights(flights, seed=seed, distance=cfg.distance):
            out.append(_fly_expert(world, flight, cfg, steps, labels))
    finally:
        world.close()
    return out


def _fly_expert(
    world: DroneWorld, flight: FlightSpec, cfg: ProtocolConfig, steps: int, labels: str
) -> ExpertSequence:
    frame = world.reset(
        flight.seed, start_pose(world.spec, flight, cfg, world.config.camera.hfov_deg)
    )
    pilot = ExpertPilot(flight.seed)
    dt = world.nominal_dt
    frames, out, dts = [], [], []
    for _ in range(steps):
        pilot.observe_truth(truth_of(world))
        command = pilot.act(frame, dt)
        frames.append(np.array(frame, dtype=np.uint8))
        out.append(frame_label(world, command, labels))  # as collect_run labels a recorded frame
        dts.append(dt)
        frame, dt = world.step(command)
    return ExpertSequence(np.stack(frames), np.asarray(out), np.asarray(dts), flight.slot)


def policy_outputs(policy: Policy, sequences: list[ExpertSequence]) -> list[np.ndarray]:
    """The policy's commands [T, 4] over each sequence's frames, from a reset, frame by frame."""
    outs = []
    for seq in sequences:
        policy.reset()
        outs.append(
            np.stack(
                [
                    np.asarray(policy.act(f, d), dtype=np.float64).reshape(OUTPUTS)
                    for f, d in zip(seq.frames, seq.dt, strict=True)
                ]
            )
        )
    return outs


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    if a.std() == 0 or b.std() == 0:
        return 0.0
    return float(np.corrcoef(a, b)[0, 1])


def best_lag(
    outputs: list[np.ndarray], labels: list[np.ndarray], channel: int = 3, max_lag: int = 15
) -> tuple[int, float]:
    """(k, corr) with k in 0..max_lag maximising corr(output[t], label[t - k]) over all
    sequences."""
    best = (0, -np.inf)
    for k in range(max_lag + 1):
        if not any(len(y) > k + 1 for y in outputs):
            break
        a = np.concatenate([y[k:, channel] for y in outputs if len(y) > k])
        b = np.concatenate([x[: len(x) - k, channel] for x in labels if len(x) > k])
        c = _corr(a, b)
        if c > best[1]:
            best = (k, c)
    return best


def agreement(outputs: list[np.ndarray], labels: list[np.ndarray], max_lag: int = 15) -> dict:
    """Per channel corr and r2 of outputs against labels (lists of [T, 4]), and the yaw lag."""
    y, x = np.concatenate(outputs), np.concatenate(labels)
    out: dict = {}
    for k, name in enumerate(CHANNELS):
        var = float(x[:, k].var())
        r2 = 1.0 - float(((y[:, k] - x[:, k]) ** 2).mean()) / var if var > 0 else float("nan")
        out[name] = {"corr": round(_corr(y[:, k], x[:, k]), 3), "r2": round(r2, 3)}
    lag, corr = best_lag(outputs, labels, 3, max_lag)
    out["yaw_lag_steps"] = lag
    out["yaw_lag_corr"] = round(corr, 3)
    return out


def openloop_report(policy: Policy, sequences: list[ExpertSequence]) -> dict:
    """:func:`agreement` of ``policy`` on ``sequences`` (see the module docstring)."""
    return agreement(policy_outputs(policy, sequences), [s.labels for s in sequences])
